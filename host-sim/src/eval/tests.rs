//! Analytic checks of the metrics.

use super::*;
use nalgebra::{Translation3, Vector3};

/// Frame period of the test trajectories (s).
const DT: f64 = 0.05;
/// Step between frames on straight test paths (m): a power of two, so that positions,
/// path lengths and the ETHL segment lengths are all exact in floating point.
const STEP: f64 = 1.0 / 64.0;

fn stamp(poses: &[Pose]) -> Vec<Stamped> {
    poses
        .iter()
        .enumerate()
        .map(|(k, p)| Stamped {
            t: k as f64 * DT,
            pose: *p,
        })
        .collect()
}

/// A straight path along camera z (forward), `STEP` per frame, camera rotation identity.
fn straight(n: usize) -> Vec<Pose> {
    (0..n)
        .map(|k| Pose::translation(0.0, 0.0, k as f64 * STEP))
        .collect()
}

/// A curved, non-planar path with changing orientation, starting at the identity.
fn curved(n: usize) -> Vec<Pose> {
    (0..n)
        .map(|k| {
            let s = k as f64 * 0.02;
            Pose::new(
                Vector3::new(s.sin() * 2.0, 0.3 * (0.7 * s).sin(), 2.0 - 2.0 * s.cos()),
                Vector3::new(0.1 * (1.3 * s).sin(), s * 0.5, 0.05 * s),
            )
        })
        .collect()
}

/// A dead-reckoned estimate of `gt`: each relative motion is followed by an extra
/// rotation about camera y of `yaw_per_m` (rad/m) times the step length, and an extra
/// translation of `offset` (m) in camera coordinates.
fn drifting(gt: &[Pose], yaw_per_m: f64, offset: Vector3<f64>) -> Vec<Pose> {
    let mut est = vec![gt[0]];
    for w in gt.windows(2) {
        let rel = w[0].inverse() * w[1];
        let step = rel.translation.vector.norm();
        let extra = Pose::from_parts(
            Translation3::from(offset),
            UnitQuaternion::from_axis_angle(&Vector3::y_axis(), yaw_per_m * step),
        );
        let last = *est.last().unwrap();
        est.push(last * rel * extra);
    }
    est
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

#[test]
fn identical_trajectories_have_zero_errors() {
    let gt = stamp(&curved(400));
    let r = evaluate(&gt, &gt, &EvalOptions::of(DatasetKind::Ethl)).unwrap();
    assert_eq!(
        (r.frames_total, r.frames_tracked, r.est_unmatched),
        (400, 400, 0)
    );
    assert_eq!(r.tracked_percent, 100.0);
    assert!(r.path_length_m > 7.0, "{}", r.path_length_m);
    assert!(
        r.per_length.iter().all(|l| l.segments > 0),
        "{:?}",
        r.per_length
    );
    assert!(r.trans_err_percent.unwrap() < 1e-9);
    assert!(r.rot_err_deg_per_m.unwrap() < 1e-9);
    assert_eq!(r.ate_rmse_m.unwrap(), 0.0);
    assert!(
        r.ate_aligned_rmse_m.unwrap() < 1e-9,
        "{}",
        r.ate_aligned_rmse_m.unwrap()
    );
    assert_eq!(r.rpe_pairs, 399);
    assert!(r.rpe_trans_rmse_m.unwrap() < 1e-12);
    assert!(r.rpe_rot_rmse_deg.unwrap() < 1e-9);
    let path = errors_along_path(&gt, &gt, DEFAULT_MAX_DT).unwrap();
    assert_eq!(path.len(), 400);
    assert!(path
        .iter()
        .all(|p| p.trans_err_m == 0.0 && p.rot_err_deg < 1e-9));
}

#[test]
fn scale_drift_of_one_percent_gives_one_percent() {
    // Straight path, but with a camera that turns while moving.
    let gt: Vec<Pose> = straight(400)
        .iter()
        .enumerate()
        .map(|(k, p)| {
            let a = k as f64 * 0.01;
            Pose::from_parts(
                p.translation,
                UnitQuaternion::from_euler_angles(a.sin(), a, 0.3 * a),
            )
        })
        .collect();
    let est: Vec<Pose> = gt
        .iter()
        .map(|p| Pose::from_parts(Translation3::from(p.translation.vector * 1.01), p.rotation))
        .collect();
    let r = evaluate(
        &stamp(&gt),
        &stamp(&est),
        &EvalOptions::of(DatasetKind::Ethl),
    )
    .unwrap();
    assert!(close(r.trans_err_percent.unwrap(), 1.0, 1e-6), "{r:?}");
    for l in &r.per_length {
        assert!(l.segments > 0);
        assert!(close(l.trans_err_percent.unwrap(), 1.0, 1e-6), "{l:?}");
        assert!(l.rot_err_deg_per_m.unwrap() < 1e-9, "{l:?}");
    }
    // Frame k is 1 % of k STEP off.
    let mean_sq = (0..400).map(|k| (k * k) as f64).sum::<f64>() / 400.0;
    assert!(
        close(r.ate_rmse_m.unwrap(), 0.01 * STEP * mean_sq.sqrt(), 1e-12),
        "{}",
        r.ate_rmse_m.unwrap()
    );
}

#[test]
fn yaw_drift_gives_its_rate_in_deg_per_m() {
    let gt = straight(400);
    let rate_deg_per_m: f64 = 2.0;
    let est = drifting(&gt, rate_deg_per_m.to_radians(), Vector3::zeros());
    let r = evaluate(
        &stamp(&gt),
        &stamp(&est),
        &EvalOptions::of(DatasetKind::Ethl),
    )
    .unwrap();
    assert!(
        close(r.rot_err_deg_per_m.unwrap(), rate_deg_per_m, 1e-9),
        "{r:?}"
    );
    for l in &r.per_length {
        assert!(l.segments > 0);
        assert!(
            close(l.rot_err_deg_per_m.unwrap(), rate_deg_per_m, 1e-9),
            "{l:?}"
        );
    }
    // The turning estimate leaves the straight line.
    assert!(r.trans_err_percent.unwrap() > 0.1);
    assert!(close(
        r.rpe_rot_mean_deg.unwrap(),
        rate_deg_per_m * STEP,
        1e-9
    ));
}

#[test]
fn segments_start_at_every_frame_and_need_both_ends_tracked() {
    let n = 300;
    let gt = stamp(&straight(n));
    let r = evaluate(&gt, &gt, &EvalOptions::of(DatasetKind::Ethl)).unwrap();
    for l in &r.per_length {
        // Segment of `steps` frames: starts 0 ..= n - 1 - steps.
        let steps = (l.length_m / STEP) as usize;
        assert_eq!(l.segments, n - steps, "{l:?}");
    }
    assert_eq!(
        r.segments_used,
        r.per_length.iter().map(|l| l.segments).sum::<usize>()
    );
    // Only the even frames tracked: start and end both even (every step count is even).
    let even: Vec<Stamped> = gt.iter().step_by(2).copied().collect();
    let r = evaluate(&gt, &even, &EvalOptions::of(DatasetKind::Ethl)).unwrap();
    assert_eq!(r.frames_tracked, n / 2);
    for l in &r.per_length {
        let steps = (l.length_m / STEP) as usize;
        assert_eq!(l.segments, (n - steps).div_ceil(2), "{l:?}");
    }
}

#[test]
fn lost_tracking_counts_and_errors_cover_the_tracked_frames() {
    let (n, k) = (400, 250);
    let gt = stamp(&curved(n));
    let est = stamp(&drifting(
        &curved(n),
        0.02,
        Vector3::new(0.0005, -0.0002, 0.001),
    ));
    let opts = EvalOptions::of(DatasetKind::Ethl);
    let lost = evaluate(&gt, &est[..k], &opts).unwrap();
    let first_k = evaluate(&gt[..k], &est[..k], &opts).unwrap();
    assert_eq!((lost.frames_total, lost.frames_tracked), (n, k));
    assert_eq!(lost.tracked_percent, k as f64 / n as f64 * 100.0);
    assert_eq!(first_k.tracked_percent, 100.0);
    assert!(lost.trans_err_percent.unwrap() > 0.1 && lost.rot_err_deg_per_m.unwrap() > 0.1);
    assert_eq!(lost.trans_err_percent, first_k.trans_err_percent);
    assert_eq!(lost.rot_err_deg_per_m, first_k.rot_err_deg_per_m);
    assert_eq!(lost.segments_used, first_k.segments_used);
    assert_eq!(lost.per_length, first_k.per_length);
    assert_eq!(lost.ate_rmse_m.unwrap(), first_k.ate_rmse_m.unwrap());
    assert_eq!(
        lost.ate_aligned_rmse_m.unwrap(),
        first_k.ate_aligned_rmse_m.unwrap()
    );
    assert_eq!(lost.rpe_trans_rmse_m, first_k.rpe_trans_rmse_m);
    assert_eq!(lost.rpe_rot_rmse_deg, first_k.rpe_rot_rmse_deg);
    assert!(lost.path_length_m > first_k.path_length_m);
}

#[test]
fn rigidly_moved_estimate_aligns_to_zero() {
    let gt = curved(300);
    let motion = Pose::new(Vector3::new(0.5, -1.0, 0.2), Vector3::new(0.3, -0.2, 0.6));
    let est: Vec<Pose> = gt.iter().map(|p| motion * p).collect();
    let r = evaluate(
        &stamp(&gt),
        &stamp(&est),
        &EvalOptions::of(DatasetKind::Ethl),
    )
    .unwrap();
    assert!(r.ate_rmse_m.unwrap() > 0.5, "{}", r.ate_rmse_m.unwrap());
    assert!(
        r.ate_aligned_rmse_m.unwrap() < 1e-9,
        "{}",
        r.ate_aligned_rmse_m.unwrap()
    );
    // Relative motions do not see a fixed transform of the world.
    assert!(r.trans_err_percent.unwrap() < 1e-9 && r.rot_err_deg_per_m.unwrap() < 1e-9);
    assert!(r.rpe_trans_rmse_m.unwrap() < 1e-9);
}

#[test]
fn align_se3_rejects_bad_input() {
    let p = [Vector3::new(1.0, 2.0, 3.0)];
    assert!(align_se3(&[], &[]).is_none());
    assert!(align_se3(&p, &[]).is_none());
    assert!(align_se3(&[Vector3::new(f64::NAN, 0.0, 0.0)], &p).is_none());
    // One point: a pure translation onto it.
    let t = align_se3(&[Vector3::zeros()], &p).unwrap();
    assert!((t.translation.vector - p[0]).norm() < 1e-12);
}

#[test]
fn short_path_has_no_segment_errors() {
    // 12 / 64 = 0.1875 m, shorter than ETHL's shortest segment of 0.25 m.
    let gt = stamp(&straight(13));
    let est = stamp(&drifting(&straight(13), 0.1, Vector3::new(0.001, 0.0, 0.0)));
    let r = evaluate(&gt, &est, &EvalOptions::of(DatasetKind::Ethl)).unwrap();
    assert_eq!(r.segments_used, 0);
    assert_eq!((r.trans_err_percent, r.rot_err_deg_per_m), (None, None));
    assert!(r
        .per_length
        .iter()
        .all(|l| l.segments == 0 && l.trans_err_percent.is_none()));
    assert!(r.ate_rmse_m.unwrap() > 0.0 && r.rpe_trans_rmse_m.is_some());
    let text = r.to_string();
    assert!(text.contains("trans. error        n/a"), "{text}");
    assert!(text.contains("rot. error          n/a"), "{text}");
    let json = serde_json::to_value(&r).unwrap();
    assert!(json["trans_err_percent"].is_null() && json["rot_err_deg_per_m"].is_null());
    assert!(json["per_length"][0]["trans_err_percent"].is_null());
    assert!(json["ate_rmse_m"].is_f64());
    // A segment that fits gives numbers.
    let r = evaluate(&gt, &est, &EvalOptions::with_segments(&[0.125])).unwrap();
    assert!(r.trans_err_percent.is_some() && !r.to_string().contains("n/a"));
}

#[test]
fn rpe_follows_constant_step_error() {
    let gt = straight(50);
    let eps = 0.003;
    let est = drifting(&gt, 0.0, Vector3::new(eps, 0.0, 0.0));
    let mut opts = EvalOptions::of(DatasetKind::Ethl);
    let r = evaluate(&stamp(&gt), &stamp(&est), &opts).unwrap();
    assert_eq!(r.rpe_pairs, 49);
    assert!(close(r.rpe_trans_rmse_m.unwrap(), eps, 1e-12));
    assert!(close(r.rpe_trans_mean_m.unwrap(), eps, 1e-12));
    assert!(r.rpe_rot_rmse_deg.unwrap() < 1e-12);
    opts.rpe_delta = 2;
    let r = evaluate(&stamp(&gt), &stamp(&est), &opts).unwrap();
    assert_eq!(r.rpe_pairs, 48);
    assert!(close(r.rpe_trans_rmse_m.unwrap(), 2.0 * eps, 1e-12));
    // One tracked frame: no pair.
    let r = evaluate(
        &stamp(&gt),
        &stamp(&est)[..1],
        &EvalOptions::of(DatasetKind::Ethl),
    )
    .unwrap();
    assert_eq!(
        (r.rpe_pairs, r.rpe_trans_rmse_m, r.rpe_rot_mean_deg),
        (0, None, None)
    );
    assert!(r.to_string().contains("RPE trans           n/a"));
}

#[test]
fn association_tolerates_jitter_and_counts_unmatched() {
    let gt = stamp(&curved(100));
    let mut est: Vec<Stamped> = Vec::new();
    for (k, s) in gt.iter().enumerate() {
        if (40..60).contains(&k) {
            continue; // lost, then relocalized
        }
        let jitter = if k % 2 == 0 { 0.009 } else { -0.009 };
        est.push(Stamped {
            t: s.t + jitter,
            ..*s
        });
    }
    // A second pose for frame 10, further in time than the first: not used.
    est.insert(
        11,
        Stamped {
            t: gt[10].t + 0.015,
            pose: Pose::identity(),
        },
    );
    // A pose between frames, too far from both.
    est.push(Stamped {
        t: gt[99].t + 0.025,
        pose: Pose::identity(),
    });
    let r = evaluate(&gt, &est, &EvalOptions::of(DatasetKind::Ethl)).unwrap();
    assert_eq!(
        (r.frames_tracked, r.est_poses, r.est_unmatched),
        (80, 82, 2)
    );
    assert_eq!(r.tracked_percent, 80.0);
    // Had the identity poses been used, these would not be 0.
    assert_eq!(r.ate_rmse_m.unwrap(), 0.0);
    assert!(r.trans_err_percent.unwrap() < 1e-9);
    // A tighter tolerance drops the jittered poses.
    let opts = EvalOptions {
        max_dt: 0.005,
        ..EvalOptions::of(DatasetKind::Ethl)
    };
    let e = evaluate(&gt, &est, &opts).unwrap_err().to_string();
    assert!(
        e.contains("none of the 82 estimated poses") && e.contains("within 0.005 s"),
        "{e}"
    );
}

#[test]
fn errors_along_path_lists_tracked_frames() {
    let gt = stamp(&straight(20));
    let offset = Pose::from_parts(
        Translation3::new(0.1, 0.0, 0.0),
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 3f64.to_radians()),
    );
    let est: Vec<Stamped> = gt
        .iter()
        .enumerate()
        .filter(|(k, _)| k % 3 != 1)
        .map(|(_, s)| Stamped {
            t: s.t,
            pose: s.pose * offset,
        })
        .collect();
    let path = errors_along_path(&gt, &est, DEFAULT_MAX_DT).unwrap();
    assert_eq!(path.len(), est.len());
    for (p, s) in path.iter().zip(&est) {
        assert_eq!(p.t, s.t);
        assert_eq!(p.distance_m, s.pose.translation.vector.z);
        assert!(close(p.trans_err_m, 0.1, 1e-12));
        assert!(close(p.rot_err_deg, 3.0, 1e-9));
    }
}

#[test]
fn bad_options_and_inputs_are_errors() {
    let gt = stamp(&straight(10));
    for opts in [
        EvalOptions::with_segments(&[]),
        EvalOptions::with_segments(&[1.0, -0.5]),
        EvalOptions::with_segments(&[f64::NAN]),
        EvalOptions {
            max_dt: f64::INFINITY,
            ..EvalOptions::of(DatasetKind::Ethl)
        },
        EvalOptions {
            rpe_delta: 0,
            ..EvalOptions::of(DatasetKind::Ethl)
        },
    ] {
        assert!(
            matches!(evaluate(&gt, &gt, &opts), Err(Error::Usage(_))),
            "{opts:?}"
        );
    }
    let opts = EvalOptions::of(DatasetKind::Ethl);
    assert!(evaluate(&[], &gt, &opts)
        .unwrap_err()
        .to_string()
        .contains("ground truth has no"));
    // An empty estimate is not an error but 0 % tracked (see `nothing_tracked_...`).
    let mut bad = gt.clone();
    bad[3].pose.translation.vector.x = f64::NAN;
    assert!(evaluate(&gt, &bad, &opts)
        .unwrap_err()
        .to_string()
        .contains("pose 4"));
    bad = gt.clone();
    bad.swap(2, 5);
    assert!(evaluate(&bad, &gt, &opts)
        .unwrap_err()
        .to_string()
        .contains("decreases"));
    assert_eq!(
        EvalOptions::of(DatasetKind::Vkitti).segments,
        crate::data::kind::VKITTI_SEGMENTS_M
    );
    assert_eq!(EvalOptions::of(DatasetKind::Kitti).segments[4], 800.0);
}

#[test]
fn nothing_tracked_is_zero_percent_without_errors() {
    let gt: Vec<Stamped> = (0..10)
        .map(|i| Stamped {
            t: i as f64 * 0.1,
            pose: Pose::translation(0.1 * i as f64, 0.0, 0.0),
        })
        .collect();
    let r = evaluate(&gt, &[], &EvalOptions::of(DatasetKind::Ethl)).unwrap();
    assert_eq!(
        (r.frames_total, r.frames_tracked, r.tracked_percent),
        (10, 0, 0.0)
    );
    assert!(r.ate_rmse_m.is_none() && r.trans_err_percent.is_none());
}

/// Five frames 0.25 m apart along x (exact in floating point), identity orientation.
fn quarter_steps() -> Vec<Stamped> {
    stamp(
        &(0..5)
            .map(|k| Pose::translation(0.25 * k as f64, 0.0, 0.0))
            .collect::<Vec<_>>(),
    )
}

/// The estimate of the hand-computed example: frame 1 is 3 cm off and turned 1 deg, frame 2
/// is 4 cm off, frame 3 is lost and frame 4 is 0.5 m off.
fn hand_example(gt: &[Stamped]) -> Vec<Stamped> {
    let turned = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 1f64.to_radians());
    let poses = [
        (0, Pose::translation(0.0, 0.0, 0.0)),
        (
            1,
            Pose::from_parts(Translation3::new(0.25, 0.03, 0.0), turned),
        ),
        (2, Pose::translation(0.5, 0.0, 0.04)),
        (4, Pose::translation(1.0, 0.5, 0.0)),
    ];
    poses
        .iter()
        .map(|&(k, pose)| Stamped { t: gt[k].t, pose })
        .collect()
}

#[test]
fn paper_metrics_match_a_hand_computed_example() {
    let gt = quarter_steps();
    let r = evaluate(&gt, &hand_example(&gt), &EvalOptions::of(DatasetKind::Ethl)).unwrap();
    // Ours: 4 of 5 frames tracked over the run; the paper's: frames 0-2 before the loss.
    assert_eq!(r.tracked_percent, 80.0);
    let p = &r.paper;
    assert_eq!(p.frames_before_loss, 3);
    assert_eq!(p.tracked_before_loss_percent, 60.0);
    assert_eq!(p.path_length_m, 0.5);
    // Mean position error (0 + 0.03 + 0.04) / 3 m over 0.5 m of path, in percent.
    assert!(close(
        p.trans_err_percent.unwrap(),
        0.07 / 3.0 / 0.5 * 100.0,
        1e-9
    ));
    // Mean angle (0 + 1 + 0) / 3 deg over 0.5 m.
    assert!(close(p.rot_err_deg_per_m.unwrap(), 1.0 / 3.0 / 0.5, 1e-9));
    // Frames 0, 1 and 2 are within 5 cm / 3 deg; frame 4 is not.
    let c = &r.gt_check;
    assert_eq!((c.tracked_within, c.tracked_beyond), (3, 1));
    assert_eq!(c.tracked_within_percent, 60.0);
    assert_eq!((c.lost_within, c.lost_beyond), (None, None));
}

#[test]
fn lost_frames_near_ground_truth_are_counted() {
    let gt = quarter_steps();
    let opts = EvalOptions::of(DatasetKind::Ethl);
    let mut r = evaluate(&gt, &hand_example(&gt), &opts).unwrap();
    // Frame 3 was called lost, but its reported pose is 1 cm from ground truth.
    let lost = [Stamped {
        t: gt[3].t,
        pose: Pose::translation(0.75, 0.01, 0.0),
    }];
    r.gt_check.add_lost(&gt, &lost, &opts).unwrap();
    assert_eq!(
        (r.gt_check.lost_within, r.gt_check.lost_beyond),
        (Some(1), Some(0))
    );
    // A tighter tolerance puts it (and frames 1 and 2) beyond.
    let tight = EvalOptions {
        within_m: 0.005,
        ..EvalOptions::of(DatasetKind::Ethl)
    };
    let mut r = evaluate(&gt, &hand_example(&gt), &tight).unwrap();
    r.gt_check.add_lost(&gt, &lost, &tight).unwrap();
    assert_eq!(
        (r.gt_check.tracked_within, r.gt_check.tracked_beyond),
        (1, 3)
    );
    assert_eq!(
        (r.gt_check.lost_within, r.gt_check.lost_beyond),
        (Some(0), Some(1))
    );
    // No lost frames: zero, not unknown.
    r.gt_check.add_lost(&gt, &[], &tight).unwrap();
    assert_eq!(r.gt_check.lost_within, Some(0));
}

#[test]
fn paper_metrics_use_only_the_frames_before_the_first_loss() {
    let gt = stamp(&curved(300));
    let good = drifting(
        &gt.iter().map(|s| s.pose).collect::<Vec<_>>(),
        0.01,
        Vector3::new(0.0, 0.0, 1e-4),
    );
    // Frames 0-119 follow the drifting estimate; 120 is lost; after it, garbage.
    let mut est: Vec<Stamped> = stamp(&good)[..120].to_vec();
    for s in &stamp(&good)[121..] {
        est.push(Stamped {
            t: s.t,
            pose: Pose::translation(5.0, -3.0, 2.0) * s.pose,
        });
    }
    let opts = EvalOptions::of(DatasetKind::Ethl);
    let full = evaluate(&gt, &est, &opts).unwrap();
    let prefix = evaluate(&gt, &est[..120], &opts).unwrap();
    assert_eq!(full.paper, prefix.paper);
    assert_eq!(full.paper.frames_before_loss, 120);
    assert!(close(full.paper.tracked_before_loss_percent, 40.0, 1e-9));
    assert!(close(full.tracked_percent, 299.0 / 3.0, 1e-9));
    assert!(full.paper.trans_err_percent.unwrap() > 0.0);
    // The garbage after the loss does count in the whole-run figures.
    assert!(full.ate_rmse_m.unwrap() > 10.0 * prefix.ate_rmse_m.unwrap());
}

#[test]
fn a_prefix_without_path_has_no_paper_errors() {
    let gt = quarter_steps();
    // Only frame 0 before the first loss: no path length, no figure (not a division by 0).
    let est = hand_example(&gt)
        .into_iter()
        .filter(|s| s.t != gt[1].t)
        .collect::<Vec<_>>();
    let r = evaluate(&gt, &est, &EvalOptions::of(DatasetKind::Ethl)).unwrap();
    assert_eq!(r.paper.frames_before_loss, 1);
    assert_eq!(r.paper.tracked_before_loss_percent, 20.0);
    assert_eq!(
        (r.paper.trans_err_percent, r.paper.rot_err_deg_per_m),
        (None, None)
    );
    // Nothing tracked at all.
    let r = evaluate(&gt, &[], &EvalOptions::of(DatasetKind::Ethl)).unwrap();
    assert_eq!(r.paper.frames_before_loss, 0);
    assert_eq!(r.paper.trans_err_percent, None);
    assert_eq!(r.gt_check.tracked_within, 0);
}

#[test]
fn ground_truth_tolerances_are_validated() {
    for (m, deg) in [(-0.01, 3.0), (0.05, f64::NAN), (f64::INFINITY, 3.0)] {
        let opts = EvalOptions {
            within_m: m,
            within_deg: deg,
            ..EvalOptions::of(DatasetKind::Ethl)
        };
        assert!(matches!(opts.validate(), Err(Error::Usage(_))), "{m} {deg}");
    }
}
