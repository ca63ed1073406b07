//! The message's `quality` figure from the tracker's own quality statistics.
//!
//! MAVLink's `ODOMETRY.quality` is a percentage: -1 means the odometry failed, 0 that the
//! quality is unknown, 1 the worst and 100 the best. A tracked frame passed every test of
//! the tracker's tracked/lost decision (`tracker_core::vo`); how far it is from failing is
//! the smallest of three margins, each 0 at the decision's threshold and 1 at the ideal:
//!
//! | statistic | 0 at | 1 at |
//! |---|---|---|
//! | inlier ratio | `min_inlier_ratio` | 1 (every visible point an inlier) |
//! | visible ratio | `min_visible_ratio` | 1 (every keyframe point in view) |
//! | RMS whitened residual | `max_residual_rms` | 0 |
//!
//! and the quality is `1 + round(99 * margin)`: 1 to 100. A lost frame has no quality
//! because it sends no pose (see the crate docs); 0 is never sent, since an autopilot
//! reads it as "unknown", not as "bad".

use tracker_core::vo::{QualityConfig, TrackStats};

/// The quality (1 to 100) of a tracked frame's statistics under the thresholds `q`.
pub fn quality(stats: &TrackStats, q: &QualityConfig) -> i8 {
    let margin = |value: f32, at_zero: f32, at_one: f32| {
        let m = (value - at_zero) / (at_one - at_zero);
        // NaN (a NaN statistic, or a threshold at the ideal) counts as no margin.
        if m >= 0.0 {
            m.min(1.0)
        } else {
            0.0
        }
    };
    let m = margin(stats.inlier_ratio, q.min_inlier_ratio, 1.0)
        .min(margin(stats.visible_ratio, q.min_visible_ratio, 1.0))
        .min(margin(stats.residual_rms, q.max_residual_rms, 0.0));
    1 + libm::roundf(99.0 * m) as i8
}

#[cfg(test)]
mod tests {
    use super::*;
    use tracker_core::Affine;

    fn stats(inlier_ratio: f32, visible_ratio: f32, residual_rms: f32) -> TrackStats {
        TrackStats {
            levels: Default::default(),
            inlier_ratio,
            visible_ratio,
            residual_rms,
            condition: 1.0,
            jump_translation: 0.0,
            jump_rotation: 0.0,
            affine: Affine::IDENTITY,
            hessian: [[0.0; 6]; 6],
            ..TrackStats::NONE
        }
    }

    #[test]
    fn quality_spans_one_to_a_hundred() {
        let q = QualityConfig::DEFAULT;
        assert_eq!(quality(&stats(1.0, 1.0, 0.0), &q), 100);
        // At a threshold the margin is zero, whatever the others are.
        assert_eq!(quality(&stats(q.min_inlier_ratio, 1.0, 0.0), &q), 1);
        assert_eq!(quality(&stats(1.0, q.min_visible_ratio, 0.0), &q), 1);
        assert_eq!(quality(&stats(1.0, 1.0, q.max_residual_rms), &q), 1);
        assert_eq!(quality(&stats(f32::NAN, 1.0, 0.0), &q), 1);
        // The smallest margin decides: inliers half-way (0.75 with a 0.5 threshold).
        assert_eq!(quality(&stats(0.75, 0.9, 0.3), &q), 1 + 50);
        // Residual at a third of its limit: margin 2/3.
        assert_eq!(quality(&stats(1.0, 1.0, 1.0), &q), 1 + 66);
    }

    #[test]
    fn quality_falls_as_a_statistic_worsens() {
        let q = QualityConfig::DEFAULT;
        let mut last = i8::MAX;
        for k in 0..=20 {
            let rms = 0.15 * k as f32;
            let v = quality(&stats(0.95, 0.9, rms), &q);
            assert!(v <= last && (1..=100).contains(&v), "{rms}: {v}");
            last = v;
        }
        assert_eq!(last, 1);
    }
}
