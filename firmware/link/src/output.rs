//! What goes out over the link, per frame and per second of board time.
//!
//! | message | when | content |
//! |---|---|---|
//! | `HEARTBEAT` | at board time 0 s, 1 s, 2 s, ... (checked between frames, so a beat may come up to one frame late; none is sent twice for one second) | `MAV_TYPE_ONBOARD_CONTROLLER`, `MAV_AUTOPILOT_INVALID`; `system_status` `MAV_STATE_BOOT` before the first frame, `MAV_STATE_ACTIVE` after a tracked frame, `MAV_STATE_CRITICAL` after a lost one |
//! | `ODOMETRY` | every tracked frame | capture time, body-to-local pose ([`crate::frames`]), pose covariance, no velocity (NaN), `reset_counter` ([`crate::resets`]), `estimator_type` `MAV_ESTIMATOR_TYPE_VISION`, `quality` 1-100 ([`crate::quality`]) |
//! | `VISION_POSITION_ESTIMATE` | every tracked frame, if [`Config::vision_position_estimate`] | the same pose as roll, pitch, yaw, the same covariance and `reset_counter` |
//!
//! A lost frame sends no pose at all: the tracker's pose for it is a prediction, and an
//! autopilot must not take it as a measurement. Every message gets the next sequence
//! number when it is queued; a message the full queue refuses gets none, so a gap in the
//! sequence seen by the autopilot means bytes lost on the wire, and drops are counted here.

use crate::frames::{euler, quaternion, LocalFrame, Mounting};
use crate::quality::quality;
use crate::queue::{Full, Producer};
use crate::resets::{JumpLimit, ResetCounter};
use mavlink::dialects::common::{
    MavAutopilot, MavComponent, MavEstimatorType, MavFrame, MavModeFlag, MavState, MavType,
    HEARTBEAT_DATA, ODOMETRY_DATA, VISION_POSITION_ESTIMATE_DATA,
};
use mavlink::{MAVLinkV2MessageRaw, MavHeader, MessageData};
use tracker_core::vo::QualityConfig;
use tracker_core::{Se3, Status, TrackResult};

/// What the link sends and how.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Config {
    /// MAVLink system id: the autopilot's own (1 by default), since the board is one of its
    /// components.
    pub system_id: u8,
    /// MAVLink component id (`MAV_COMP_ID_VISUAL_INERTIAL_ODOMETRY`, 197, by default).
    pub component_id: u8,
    /// Camera mounting and map placement.
    pub mounting: Mounting,
    /// Also send `VISION_POSITION_ESTIMATE` with each `ODOMETRY` (for autopilots or
    /// settings that read only that message).
    pub vision_position_estimate: bool,
    /// Keyframe switches that count as a jump (a reset).
    pub jump: JumpLimit,
    /// The tracker's tracked/lost thresholds, the scale of `quality`.
    pub quality: QualityConfig,
}

impl Config {
    /// The defaults: system 1, component 197, a forward-looking camera, local FRD, no
    /// `VISION_POSITION_ESTIMATE`, the tracker's default thresholds.
    pub const DEFAULT: Config = Config {
        system_id: 1,
        component_id: MavComponent::MAV_COMP_ID_VISUAL_INERTIAL_ODOMETRY as u8,
        mounting: Mounting::FORWARD,
        vision_position_estimate: false,
        jump: JumpLimit::DEFAULT,
        quality: QualityConfig::DEFAULT,
    };
}

/// The messages of one tracked frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrameMessages {
    /// `ODOMETRY.quality`.
    pub quality: i8,
    /// `reset_counter` after this frame.
    pub reset_counter: u8,
    /// Whether this frame incremented it.
    pub reset: bool,
    /// The `ODOMETRY`: queued (stream position just past it) or dropped.
    pub odometry: Result<u32, Full>,
    /// The `VISION_POSITION_ESTIMATE`, when configured.
    pub vision_position_estimate: Option<Result<u32, Full>>,
}

/// Messages queued so far, by kind.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Counts {
    /// `HEARTBEAT`s.
    pub heartbeats: u32,
    /// `ODOMETRY`s.
    pub odometry: u32,
    /// `VISION_POSITION_ESTIMATE`s.
    pub vision_position_estimates: u32,
}

/// The link's sending side over a session.
pub struct Output<'q, const N: usize> {
    cfg: Config,
    tx: Producer<'q, N>,
    hz: u64,
    seq: u8,
    next_heartbeat: u64,
    state: MavState,
    resets: ResetCounter,
    counts: Counts,
}

impl<'q, const N: usize> Output<'q, N> {
    /// An output queueing into `tx`, with a board clock of `hz` counts per second.
    ///
    /// # Panics
    /// When `hz` is 0.
    pub fn new(cfg: Config, tx: Producer<'q, N>, hz: u64) -> Self {
        assert!(hz > 0, "a clock of 0 Hz");
        Output {
            cfg,
            tx,
            hz,
            seq: 0,
            next_heartbeat: 0,
            state: MavState::MAV_STATE_BOOT,
            resets: ResetCounter::new(cfg.jump),
            counts: Counts::default(),
        }
    }

    /// The queue's producer end (queued bytes, drops, the link's progress).
    pub fn queue(&self) -> &Producer<'q, N> {
        &self.tx
    }

    /// Messages queued so far.
    pub fn counts(&self) -> Counts {
        self.counts
    }

    /// The reset counter (with its recovery and jump counts).
    pub fn resets(&self) -> &ResetCounter {
        &self.resets
    }

    /// Microseconds of board time at clock count `ticks`.
    pub fn micros(&self, ticks: u64) -> u64 {
        ticks / self.hz * 1_000_000 + ticks % self.hz * 1_000_000 / self.hz
    }

    fn send<D: MessageData>(&mut self, data: &D) -> Result<u32, Full> {
        let mut raw = MAVLinkV2MessageRaw::new();
        let header = MavHeader {
            system_id: self.cfg.system_id,
            component_id: self.cfg.component_id,
            sequence: self.seq,
        };
        raw.serialize_message_data(header, data);
        let end = self.tx.push(raw.raw_bytes())?;
        self.seq = self.seq.wrapping_add(1);
        Ok(end)
    }

    /// Queues a `HEARTBEAT` when one is due at clock count `now`; `None` when none is.
    pub fn heartbeat(&mut self, now: u64) -> Option<Result<u32, Full>> {
        if now < self.next_heartbeat {
            return None;
        }
        // The next whole second after `now` (a late beat is not followed by a burst).
        self.next_heartbeat = (now / self.hz + 1) * self.hz;
        let sent = self.send(&HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype: MavType::MAV_TYPE_ONBOARD_CONTROLLER,
            autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
            base_mode: MavModeFlag::empty(),
            system_status: self.state,
            mavlink_version: 3,
        });
        self.counts.heartbeats += sent.is_ok() as u32;
        Some(sent)
    }

    /// Takes one frame's result: `capture` is the clock count when its image was taken,
    /// `reference` the camera-to-world pose of the keyframe it was aligned against and
    /// `keyframe` that keyframe's map index (relocalization). Queues its pose messages when
    /// it was tracked; `None` (nothing sent) when it was lost.
    pub fn frame(
        &mut self,
        capture: u64,
        result: &TrackResult,
        reference: Option<Se3>,
        keyframe: Option<usize>,
    ) -> Option<FrameMessages> {
        let tracked = result.status == Status::Tracked;
        let reset = self.resets.update(tracked, keyframe, &result.stats);
        if !tracked {
            self.state = MavState::MAV_STATE_CRITICAL;
            return None;
        }
        self.state = MavState::MAV_STATE_ACTIVE;
        let m = &self.cfg.mounting;
        let pose = m.body_to_local(&result.camera_to_world);
        let mut covariance = [0.0f32; 21];
        covariance[0] = f32::NAN; // MAVLink: unknown
        if let Some(c) = reference.and_then(|k| {
            let ref_to_track = result.camera_to_world.inverse() * k;
            m.covariance(&result.stats, &ref_to_track, &pose)
        }) {
            covariance = c;
        }
        let quality = quality(&result.stats, &self.cfg.quality);
        let reset_counter = self.resets.value();
        let time_usec = self.micros(capture);
        let t = pose.translation;
        let mut unknown = [0.0f32; 21];
        unknown[0] = f32::NAN;
        let odometry = self.send(&ODOMETRY_DATA {
            time_usec,
            x: t.x,
            y: t.y,
            z: t.z,
            q: quaternion(&pose.rotation),
            vx: f32::NAN,
            vy: f32::NAN,
            vz: f32::NAN,
            rollspeed: f32::NAN,
            pitchspeed: f32::NAN,
            yawspeed: f32::NAN,
            pose_covariance: covariance,
            velocity_covariance: unknown,
            frame_id: match m.local_frame {
                LocalFrame::Frd => MavFrame::MAV_FRAME_LOCAL_FRD,
                LocalFrame::Ned => MavFrame::MAV_FRAME_LOCAL_NED,
            },
            child_frame_id: MavFrame::MAV_FRAME_BODY_FRD,
            reset_counter,
            estimator_type: MavEstimatorType::MAV_ESTIMATOR_TYPE_VISION,
            quality,
        });
        self.counts.odometry += odometry.is_ok() as u32;
        let vision_position_estimate = self.cfg.vision_position_estimate.then(|| {
            let [roll, pitch, yaw] = euler(&pose.rotation);
            let sent = self.send(&VISION_POSITION_ESTIMATE_DATA {
                usec: time_usec,
                x: t.x,
                y: t.y,
                z: t.z,
                roll,
                pitch,
                yaw,
                covariance,
                reset_counter,
            });
            self.counts.vision_position_estimates += sent.is_ok() as u32;
            sent
        });
        Some(FrameMessages {
            quality,
            reset_counter,
            reset,
            odometry,
            vision_position_estimate,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::queue::TxQueue;
    use mavlink::dialects::common::MavMessage;
    use mavlink::{MavlinkVersion, Message};
    use tracker_core::vo::TrackStats;
    use tracker_core::{Affine, LostReason, Vec3};
    extern crate std;
    use std::vec::Vec;

    /// Splits a byte stream into MAVLink 2 frames, checking each CRC.
    fn decode(bytes: &[u8]) -> Vec<(u8, MavMessage)> {
        let mut out = Vec::new();
        let mut at = 0;
        while at < bytes.len() {
            assert_eq!(bytes[at], mavlink::MAV_STX_V2, "frame start at {at}");
            let len = 12 + bytes[at + 1] as usize;
            let mut raw = MAVLinkV2MessageRaw::new();
            raw.as_mut_slice()[..len].copy_from_slice(&bytes[at..at + len]);
            assert!(raw.has_valid_crc::<MavMessage>());
            let msg = MavMessage::parse(MavlinkVersion::V2, raw.message_id(), raw.payload());
            out.push((raw.sequence(), msg.unwrap()));
            at += len;
        }
        out
    }

    fn drain<const N: usize>(c: &mut crate::queue::Consumer<'_, N>) -> Vec<u8> {
        let mut out = Vec::new();
        while !c.ready().is_empty() {
            let n = c.ready().len();
            out.extend_from_slice(c.ready());
            c.consume(n, 0);
        }
        out
    }

    fn result(tracked: bool, x: f32) -> TrackResult {
        let mut h = [[0.0f32; 6]; 6];
        for i in 0..6 {
            h[i][i] = 1e4;
        }
        TrackResult {
            camera_to_world: Se3::new(tracker_core::So3::IDENTITY, Vec3::new(x, 0.0, 0.0)),
            status: if tracked {
                Status::Tracked
            } else {
                Status::Lost(LostReason::HighResidual)
            },
            new_keyframe: false,
            stats: TrackStats {
                levels: Default::default(),
                inlier_ratio: 0.9,
                visible_ratio: 0.8,
                residual_rms: 0.5,
                condition: 0.01,
                jump_translation: 0.0,
                jump_rotation: 0.0,
                affine: Affine::IDENTITY,
                hessian: h,
                ..TrackStats::NONE
            },
        }
    }

    #[test]
    fn tracked_frames_send_odometry_lost_frames_nothing() {
        let mut q = TxQueue::<4096>::new();
        let (p, mut c) = q.split();
        let mut cfg = Config::DEFAULT;
        cfg.vision_position_estimate = true;
        let mut out = Output::new(cfg, p, 1000);
        assert!(out.heartbeat(0).unwrap().is_ok());
        // Each frame aligned against a keyframe at its own pose (ref_to_track = identity).
        let mut frame = |t, tracked, x| {
            let r = result(tracked, x);
            out.frame(t, &r, Some(r.camera_to_world), Some(0))
        };
        let a = frame(1500, true, 0.5).unwrap();
        assert!(frame(1600, false, 0.6).is_none());
        let b = frame(1700, true, 0.7).unwrap();
        assert_eq!((a.reset_counter, b.reset_counter, b.reset), (0, 1, true));
        assert!(out.heartbeat(1999).is_some_and(|r| r.is_ok()));
        assert!(out.heartbeat(1999).is_none(), "one beat per second");
        let msgs = decode(&drain(&mut c));
        let seqs: Vec<u8> = msgs.iter().map(|(s, _)| *s).collect();
        assert_eq!(seqs, [0, 1, 2, 3, 4, 5]);
        let names: Vec<&str> = msgs.iter().map(|(_, m)| m.message_name()).collect();
        assert_eq!(
            names,
            [
                "HEARTBEAT",
                "ODOMETRY",
                "VISION_POSITION_ESTIMATE",
                "ODOMETRY",
                "VISION_POSITION_ESTIMATE",
                "HEARTBEAT"
            ]
        );
        let MavMessage::ODOMETRY(o) = &msgs[3].1 else {
            panic!()
        };
        // Camera x (right) is the vehicle's y in local FRD; capture 1.7 s of a 1 kHz clock.
        assert_eq!((o.time_usec, o.x, o.y, o.z), (1_700_000, 0.0, 0.7, 0.0));
        assert_eq!(o.q, [1.0, 0.0, 0.0, 0.0]);
        assert_eq!(
            (o.reset_counter, o.frame_id, o.child_frame_id),
            (
                1,
                MavFrame::MAV_FRAME_LOCAL_FRD,
                MavFrame::MAV_FRAME_BODY_FRD
            )
        );
        assert!(o.quality >= 1 && o.vx.is_nan() && o.velocity_covariance[0].is_nan());
        // Diagonal information 1e4, rms 0.5: variance 0.25e-4 on every axis.
        assert!(
            (o.pose_covariance[0] - 0.25e-4).abs() < 1e-9,
            "{:?}",
            o.pose_covariance
        );
        let MavMessage::HEARTBEAT(h) = &msgs[5].1 else {
            panic!()
        };
        assert_eq!(h.system_status, MavState::MAV_STATE_ACTIVE);
        assert_eq!(
            out.counts(),
            Counts {
                heartbeats: 2,
                odometry: 2,
                vision_position_estimates: 2
            }
        );
    }

    #[test]
    fn a_full_queue_drops_messages_without_using_sequence_numbers() {
        let mut q = TxQueue::<512>::new();
        let (p, mut c) = q.split();
        let mut out = Output::new(Config::DEFAULT, p, 1000);
        let mut sent = 0;
        for k in 0..5 {
            let m = out.frame(k, &result(true, k as f32), None, None).unwrap();
            sent += m.odometry.is_ok() as u32;
            assert!(m.vision_position_estimate.is_none());
        }
        // 245-byte frames: two fit in 512 bytes.
        assert_eq!((sent, out.queue().dropped()), (2, 3));
        let first = decode(&drain(&mut c));
        let m = out.frame(9, &result(true, 9.0), None, None).unwrap();
        assert!(m.odometry.is_ok());
        let second = decode(&drain(&mut c));
        let seqs: Vec<u8> = first.iter().chain(&second).map(|(s, _)| *s).collect();
        assert_eq!(seqs, [0, 1, 2]);
        // Without a reference keyframe the covariance is unknown.
        let MavMessage::ODOMETRY(o) = &second[0].1 else {
            panic!()
        };
        assert!(o.pose_covariance[0].is_nan() && o.pose_covariance[1..].iter().all(|v| *v == 0.0));
    }

    #[test]
    fn micros_do_not_overflow() {
        let mut q = TxQueue::<256>::new();
        let (p, _) = q.split();
        let out = Output::new(Config::DEFAULT, p, 480_000_000);
        assert_eq!(
            out.micros(480_000_000 * 3600 * 24 * 365),
            3600 * 24 * 365 * 1_000_000
        );
        assert_eq!(out.micros(480), 1);
    }
}
