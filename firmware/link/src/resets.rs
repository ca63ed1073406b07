//! MAVLink's `reset_counter`: incremented whenever the published pose may jump, so that the
//! autopilot re-anchors its external-vision input instead of fusing the jump as motion.
//!
//! The counter (wrapping at 255, as MAVLink specifies) goes up on a tracked frame that is
//! - a *recovery*: the previous frame was lost (the tracker's `RelocStats::recoveries`
//!   counts the same frames); the pose after a gap comes from a new alignment, not from the
//!   motion the autopilot last saw;
//! - a *keyframe-map jump*: relocalization moved to another map keyframe than the previous
//!   tracked frame's (what `RelocStats::keyframe_switches` counts) and the estimate lies
//!   further from the constant-velocity prediction than [`JumpLimit`] (two keyframes of a
//!   map disagree by their own drift; small disagreements are left to the filter).

use tracker_core::vo::TrackStats;

/// How far from its prediction a keyframe switch's estimate may lie without a reset.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JumpLimit {
    /// Metres.
    pub translation: f32,
    /// Radians.
    pub rotation: f32,
}

impl JumpLimit {
    /// 3 cm or 1 degree.
    pub const DEFAULT: JumpLimit = JumpLimit {
        translation: 0.03,
        rotation: 0.017_453_292,
    };
}

/// The reset counter's state over a session.
#[derive(Clone, Copy, Debug)]
pub struct ResetCounter {
    value: u8,
    limit: JumpLimit,
    was_lost: bool,
    last_keyframe: Option<usize>,
    recoveries: u32,
    jumps: u32,
}

impl ResetCounter {
    /// A counter at 0.
    pub const fn new(limit: JumpLimit) -> ResetCounter {
        ResetCounter {
            value: 0,
            limit,
            was_lost: false,
            last_keyframe: None,
            recoveries: 0,
            jumps: 0,
        }
    }

    /// The value to send with the latest tracked frame.
    pub fn value(&self) -> u8 {
        self.value
    }

    /// Recoveries counted so far.
    pub fn recoveries(&self) -> u32 {
        self.recoveries
    }

    /// Keyframe-map jumps counted so far.
    pub fn jumps(&self) -> u32 {
        self.jumps
    }

    /// Takes one frame: whether it was tracked, the map keyframe it tracked against (`None`
    /// in visual odometry) and its statistics. Returns true when it incremented the counter.
    pub fn update(&mut self, tracked: bool, keyframe: Option<usize>, stats: &TrackStats) -> bool {
        if !tracked {
            self.was_lost = true;
            return false;
        }
        let recovered = self.was_lost;
        let switched = matches!((self.last_keyframe, keyframe), (Some(a), Some(b)) if a != b);
        let jumped = switched
            && !(stats.jump_translation <= self.limit.translation
                && stats.jump_rotation <= self.limit.rotation);
        self.was_lost = false;
        if keyframe.is_some() {
            self.last_keyframe = keyframe;
        }
        self.recoveries += recovered as u32;
        self.jumps += (jumped && !recovered) as u32;
        let reset = recovered || jumped;
        if reset {
            self.value = self.value.wrapping_add(1);
        }
        reset
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tracker_core::Affine;

    fn stats(jump_translation: f32, jump_rotation: f32) -> TrackStats {
        TrackStats {
            levels: Default::default(),
            inlier_ratio: 1.0,
            visible_ratio: 1.0,
            residual_rms: 0.1,
            condition: 1.0,
            jump_translation,
            jump_rotation,
            affine: Affine::IDENTITY,
            hessian: [[0.0; 6]; 6],
            ..TrackStats::NONE
        }
    }

    #[test]
    fn recoveries_and_jumps_increment_the_counter() {
        let mut c = ResetCounter::new(JumpLimit::DEFAULT);
        let calm = stats(0.001, 0.001);
        let far = stats(0.2, 0.0);
        let turned = stats(0.0, 0.1);
        // (tracked, keyframe, stats, resets)
        let frames = [
            (true, Some(0), &calm, false),
            (true, Some(0), &far, false), // same keyframe: a jump there is motion
            (true, Some(1), &calm, false), // switch, close to the prediction
            (false, Some(1), &far, false), // lost: nothing
            (false, None, &far, false),
            (true, Some(1), &calm, true), // recovery
            (true, Some(2), &far, true),  // switch with a jump
            (true, Some(3), &turned, true),
            (true, Some(3), &turned, false),
        ];
        for (k, (tracked, kf, s, reset)) in frames.iter().enumerate() {
            assert_eq!(c.update(*tracked, *kf, s), *reset, "frame {k}");
        }
        assert_eq!((c.value(), c.recoveries(), c.jumps()), (3, 1, 2));
    }

    #[test]
    fn odometry_resets_only_on_recovery_and_the_counter_wraps() {
        let mut c = ResetCounter::new(JumpLimit::DEFAULT);
        let far = stats(1.0, 1.0);
        for _ in 0..256 {
            assert!(!c.update(true, None, &far));
            c.update(false, None, &far);
            assert!(c.update(true, None, &far));
        }
        assert_eq!((c.value(), c.recoveries()), (0, 256));
    }
}
