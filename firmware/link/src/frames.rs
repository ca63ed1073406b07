//! From the tracker's camera-to-map pose to the autopilot's body-to-local pose, and the
//! pose covariance from the tracker's own statistics.
//!
//! # Frames
//!
//! | frame | x | y | z | origin |
//! |---|---|---|---|---|
//! | camera (optical; what the tracker estimates) | right in the image | down in the image | along the optical axis, out of the lens | optical centre |
//! | map (the tracker's world: the map's or the session's frame) | whatever the map was built in; by default the camera frame at the map's origin | | | |
//! | body FRD (`MAV_FRAME_BODY_FRD`, the message's `child_frame_id`) | forward | right | down | the vehicle's reference point |
//! | local FRD (`MAV_FRAME_LOCAL_FRD`, the default `frame_id`) | forward at the origin, level | right, level | down (gravity) | fixed to the ground |
//! | local NED (`MAV_FRAME_LOCAL_NED`, for a map aligned to north) | north | east | down | fixed to the ground |
//!
//! The default mounting ([`Mounting::FORWARD`]) is a camera looking forward along the
//! vehicle's x axis, image rows level, at the body origin:
//!
//! ```text
//!   camera (optical)             body FRD               local FRD (map origin)
//!        z  forward                  x  forward              x  forward at the origin
//!       /                           /                       /
//!      o------ x  right            o------ y  right        o------ y  right
//!      |                           |                       |
//!      y  down                     z  down                 z  down (gravity)
//!
//!   camera x = body y,  camera y = body z,  camera z = body x
//! ```
//!
//! With it, the map frame is taken to be the camera frame at the map's origin on a level
//! vehicle (what `host-sim map` builds from a run that starts at the identity), so the local
//! FRD frame is the body frame at the map's origin: `map_to_local = body_to_camera⁻¹`.
//! The published pose is `body_to_local = map_to_local · camera_to_map · body_to_camera`.
//!
//! # Covariance
//! The solver's finest-level Gauss-Newton Hessian `H` (`TrackStats::hessian`) is the
//! information of the twist `δ` in `ref_to_track = estimate · exp(-δ)`, in units of the
//! whitened residuals. Its covariance is taken as `Σδ = s² H⁻¹` with `s²` the frame's mean
//! squared whitened residual (`residual_rms²`, the a-posteriori variance factor). The same
//! error seen on the vehicle is the body twist `ξ = Ad(ref_to_body) δ` (a right
//! perturbation `body_to_local · exp(ξ)`, `ξ = (ρ, φ)`), and the message's 6x6 pose
//! covariance (rows and columns `x, y, z, roll, pitch, yaw`) is that of `(R ρ, φ)`, `R` the
//! body-to-local rotation: position error along the local axes, and a small rotation about
//! the body axes, which on a near-level vehicle is the error of roll, pitch and yaw to
//! first order (whatever the heading). Correlations
//! between neighbouring pixels (interpolation, the pyramid's blur) are not modelled, so the
//! figures are optimistic; autopilots bound them from below with their own noise settings.

use tracker_core::math::{solve_spd, Mat3, Vec3};
use tracker_core::vo::TrackStats;
use tracker_core::{Se3, So3};

/// The autopilot's local frame the pose is expressed in.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LocalFrame {
    /// `MAV_FRAME_LOCAL_FRD`: forward-right-down, heading of the map's origin (no compass
    /// reference; the default for vision).
    Frd,
    /// `MAV_FRAME_LOCAL_NED`: north-east-down, for a map whose `map_to_local` is aligned to
    /// north.
    Ned,
}

/// Rotation from body FRD to the optical frame of a forward-looking camera
/// (`p_camera = R p_body`): camera x = body y, camera y = body z, camera z = body x.
pub const FORWARD_CAMERA: So3 = So3 {
    matrix: Mat3([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]),
};

/// How the camera sits on the vehicle and how the map lies in the autopilot's frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Mounting {
    /// Body FRD to camera optical frame (`p_camera = body_to_camera * p_body`): the camera's
    /// orientation, and its lens position `c` (metres, body axes) as the translation
    /// `-R c`.
    pub body_to_camera: Se3,
    /// The map (tracker world) frame to the autopilot's local frame.
    pub map_to_local: Se3,
    /// Which local frame `map_to_local` leads to.
    pub local_frame: LocalFrame,
}

impl Mounting {
    /// A forward-looking camera at the body origin, the map made from the camera at the
    /// map's origin, published in local FRD (see the module docs).
    pub const FORWARD: Mounting = Mounting {
        body_to_camera: Se3 {
            rotation: FORWARD_CAMERA,
            translation: Vec3::ZERO,
        },
        map_to_local: Se3 {
            rotation: So3 {
                matrix: Mat3([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]),
            },
            translation: Vec3::ZERO,
        },
        local_frame: LocalFrame::Frd,
    };

    /// The vehicle's pose in the local frame for the tracker's `camera_to_map` pose.
    pub fn body_to_local(&self, camera_to_map: &Se3) -> Se3 {
        self.map_to_local * *camera_to_map * self.body_to_camera
    }

    /// The MAVLink pose covariance (upper triangle of the 6x6 matrix over `x, y, z, roll,
    /// pitch, yaw`, row by row: 21 values) of `body_to_local`, from the frame's solver
    /// statistics and its keyframe-to-frame transform `ref_to_track` (see the module docs).
    /// `None` when the Hessian is not positive definite (no alignment ran, or a degenerate
    /// one) or the residual is not finite.
    pub fn covariance(
        &self,
        stats: &TrackStats,
        ref_to_track: &Se3,
        body_to_local: &Se3,
    ) -> Option<[f32; 21]> {
        let s2 = stats.residual_rms * stats.residual_rms;
        if !s2.is_finite() {
            return None;
        }
        // Sigma_delta = s2 H^-1, one column per unit vector.
        let mut sigma = [[0.0f32; 6]; 6];
        for j in 0..6 {
            let mut e = [0.0f32; 6];
            e[j] = 1.0;
            let col = solve_spd(&stats.hessian, &e)?;
            for i in 0..6 {
                sigma[i][j] = s2 * col[i];
            }
        }
        // M = blockdiag(R, I) * Ad(ref_to_body), then M Sigma M^T.
        let mut m = (self.body_to_camera.inverse() * *ref_to_track).adjoint();
        let r = &body_to_local.rotation.matrix.0;
        for j in 0..6 {
            let col = [m[0][j], m[1][j], m[2][j]];
            for i in 0..3 {
                m[i][j] = (0..3).map(|k| r[i][k] * col[k]).sum();
            }
        }
        let mut ms = [[0.0f32; 6]; 6];
        for i in 0..6 {
            for j in 0..6 {
                ms[i][j] = (0..6).map(|k| m[i][k] * sigma[k][j]).sum();
            }
        }
        let mut out = [0.0f32; 21];
        let mut n = 0;
        for i in 0..6 {
            for j in i..6 {
                out[n] = (0..6).map(|k| ms[i][k] * m[j][k]).sum();
                n += 1;
            }
        }
        out.iter().all(|v| v.is_finite()).then_some(out)
    }
}

/// The unit quaternion `[w, x, y, z]` of a rotation, with `w >= 0` (MAVLink's order).
pub fn quaternion(r: &So3) -> [f32; 4] {
    let (w, v) = r.quaternion();
    let s = if w < 0.0 { -1.0 } else { 1.0 };
    [s * w, s * v.x, s * v.y, s * v.z]
}

/// Roll, pitch and yaw (radians, z-y-x Tait-Bryan angles: `R = Rz(yaw) Ry(pitch)
/// Rx(roll)`) of a body-to-local rotation.
pub fn euler(r: &So3) -> [f32; 3] {
    let m = &r.matrix.0;
    [
        libm::atan2f(m[2][1], m[2][2]),
        libm::asinf((-m[2][0]).clamp(-1.0, 1.0)),
        libm::atan2f(m[1][0], m[0][0]),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix3, Matrix6, Rotation3, Vector3};
    use tracker_core::vo::TrackStats;
    use tracker_core::Affine;

    fn stats(hessian: [[f32; 6]; 6], rms: f32) -> TrackStats {
        TrackStats {
            levels: Default::default(),
            inlier_ratio: 1.0,
            visible_ratio: 1.0,
            residual_rms: rms,
            condition: 1.0,
            jump_translation: 0.0,
            jump_rotation: 0.0,
            affine: Affine::IDENTITY,
            hessian,
            ..TrackStats::NONE
        }
    }

    fn pose(phi: [f32; 3], t: [f32; 3]) -> Se3 {
        Se3::new(So3::exp(Vec3::from_array(phi)), Vec3::from_array(t))
    }

    fn m3(r: &So3) -> Matrix3<f64> {
        Matrix3::from_fn(|i, j| r.matrix.0[i][j] as f64)
    }

    /// The axes table of the module docs, for the default mounting.
    #[test]
    fn forward_camera_axes_map_to_frd() {
        let m = Mounting::FORWARD;
        // The camera at the map's origin is the vehicle at the local origin, level.
        let p = m.body_to_local(&Se3::IDENTITY);
        assert_eq!(p.translation, Vec3::ZERO);
        assert_eq!(p.rotation.matrix, Mat3::IDENTITY);
        // Camera moves along its optical axis, its image x (right), its image y (down).
        for (cam, local) in [
            ([0.0, 0.0, 1.0], [1.0, 0.0, 0.0]),
            ([1.0, 0.0, 0.0], [0.0, 1.0, 0.0]),
            ([0.0, 1.0, 0.0], [0.0, 0.0, 1.0]),
        ] {
            let p = m.body_to_local(&pose([0.0; 3], cam));
            assert_eq!(p.translation.to_array(), local, "camera {cam:?}");
        }
        // Camera yawed right (about its y axis, image down, by +0.3 rad): vehicle yaw +0.3.
        let p = m.body_to_local(&pose([0.0, 0.3, 0.0], [0.0; 3]));
        let e = euler(&p.rotation);
        assert!(
            (e[2] - 0.3).abs() < 1e-6 && e[0].abs() < 1e-6 && e[1].abs() < 1e-6,
            "{e:?}"
        );
        // Camera pitched up (about its x axis by +0.2: the optical axis turns to -y, up).
        let p = m.body_to_local(&pose([0.2, 0.0, 0.0], [0.0; 3]));
        let e = euler(&p.rotation);
        assert!(
            (e[1] - 0.2).abs() < 1e-6 && e[0].abs() < 1e-6 && e[2].abs() < 1e-6,
            "{e:?}"
        );
        // Camera rolled right (about its optical axis by +0.1): vehicle roll +0.1.
        let p = m.body_to_local(&pose([0.0, 0.0, 0.1], [0.0; 3]));
        let e = euler(&p.rotation);
        assert!(
            (e[0] - 0.1).abs() < 1e-6 && e[1].abs() < 1e-6 && e[2].abs() < 1e-6,
            "{e:?}"
        );
    }

    #[test]
    fn quaternion_and_euler_match_nalgebra() {
        for (phi, w) in [([0.1f32, -0.4, 0.7], 1.0), ([2.9, 0.3, -0.2], -1.0)] {
            let r = So3::exp(Vec3::from_array(phi));
            let q = quaternion(&r);
            assert!(q[0] >= 0.0);
            let reference = Rotation3::from_matrix_unchecked(m3(&r));
            let uq = nalgebra::UnitQuaternion::from_rotation_matrix(&reference);
            let s = if uq.w < 0.0 { -1.0 } else { 1.0 };
            for (a, b) in q.iter().zip([uq.w, uq.i, uq.j, uq.k]) {
                assert!((*a as f64 - s * b).abs() < 1e-6, "{q:?} vs {uq:?} ({w})");
            }
            let (roll, pitch, yaw) = reference.euler_angles();
            let e = euler(&r);
            for (a, b) in e.iter().zip([roll, pitch, yaw]) {
                assert!(
                    (*a as f64 - b).abs() < 1e-5,
                    "{e:?} vs {roll} {pitch} {yaw}"
                );
            }
        }
    }

    /// A translation-only uncertainty along the camera's optical axis is the vehicle's
    /// forward (local x) variance.
    #[test]
    fn covariance_axes_follow_the_mounting() {
        let mut h = [[0.0f32; 6]; 6];
        let info = [100.0, 400.0, 25.0, 1e4, 4e4, 9e4];
        for i in 0..6 {
            h[i][i] = info[i];
        }
        let m = Mounting::FORWARD;
        let p = m.body_to_local(&Se3::IDENTITY);
        let c = m.covariance(&stats(h, 2.0), &Se3::IDENTITY, &p).unwrap();
        // Diagonal entries of the upper triangle: 0, 6, 11, 15, 18, 20.
        let diag = [c[0], c[6], c[11], c[15], c[18], c[20]];
        // local x = camera z, local y = camera x, local z = camera y; s^2 = 4.
        let expect = [
            4.0 / 25.0,
            4.0 / 100.0,
            4.0 / 400.0,
            4.0 / 9e4,
            4.0 / 1e4,
            4.0 / 4e4,
        ];
        for (a, b) in diag.iter().zip(expect) {
            assert!((a - b).abs() <= 1e-6 * b, "{diag:?} vs {expect:?}");
        }
        assert!(c
            .iter()
            .enumerate()
            .all(|(k, v)| [0, 6, 11, 15, 18, 20].contains(&k) || *v == 0.0));
        // Yawed 90 degrees right: the forward uncertainty is now along local y; the
        // rotation variances stay roll, pitch, yaw of the body.
        let p = m.body_to_local(&pose([0.0, core::f32::consts::FRAC_PI_2, 0.0], [0.0; 3]));
        let c = m.covariance(&stats(h, 2.0), &Se3::IDENTITY, &p).unwrap();
        let diag = [c[0], c[6], c[11], c[15], c[18], c[20]];
        let expect = [
            expect[1], expect[0], expect[2], expect[3], expect[4], expect[5],
        ];
        for (a, b) in diag.iter().zip(expect) {
            assert!((a - b).abs() <= 1e-5 * b, "yawed: {diag:?} vs {expect:?}");
        }
    }

    /// The full chain against a double-precision computation from the same definitions.
    #[test]
    fn covariance_matches_a_double_precision_reference() {
        // A well-conditioned information matrix with cross terms.
        let mut h = [[0.0f32; 6]; 6];
        for i in 0..6 {
            for j in 0..6 {
                let base = if i == j { 50.0 + 30.0 * i as f32 } else { 0.0 };
                h[i][j] = base + 3.0 / (1.0 + (i as f32 - j as f32).abs());
            }
        }
        let mut m = Mounting::FORWARD;
        m.body_to_camera = pose([0.05, -0.1, 0.02], [0.03, -0.1, 0.2]) * m.body_to_camera;
        let camera_to_map = pose([0.2, -0.5, 0.1], [1.0, -0.3, 2.0]);
        let ref_to_track = pose([0.05, 0.1, -0.08], [0.1, 0.02, -0.15]);
        let p = m.body_to_local(&camera_to_map);
        let c = m.covariance(&stats(h, 0.7), &ref_to_track, &p).unwrap();

        let h64 = Matrix6::from_fn(|i, j| h[i][j] as f64);
        let sigma = h64.try_inverse().unwrap() * (0.7f64 * 0.7f64);
        let adj = |t: &Se3| {
            let r = m3(&t.rotation);
            let tv = Vector3::new(
                t.translation.x as f64,
                t.translation.y as f64,
                t.translation.z as f64,
            );
            let mut a = Matrix6::zeros();
            a.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
            a.fixed_view_mut::<3, 3>(0, 3)
                .copy_from(&(tv.cross_matrix() * r));
            a.fixed_view_mut::<3, 3>(3, 3).copy_from(&r);
            a
        };
        let ref_to_body = m.body_to_camera.inverse() * ref_to_track;
        // Position along the local axes, rotation about the body axes.
        let mut g = Matrix6::identity();
        g.fixed_view_mut::<3, 3>(0, 0).copy_from(&m3(&p.rotation));
        let full = g * adj(&ref_to_body) * sigma * adj(&ref_to_body).transpose() * g.transpose();
        let scale = full.abs().max();
        let mut n = 0;
        for i in 0..6 {
            for j in i..6 {
                assert!(
                    (c[n] as f64 - full[(i, j)]).abs() <= 1e-5 * scale,
                    "({i}, {j}): {} vs {}",
                    c[n],
                    full[(i, j)]
                );
                n += 1;
            }
        }
    }

    #[test]
    fn no_covariance_without_information() {
        let m = Mounting::FORWARD;
        let p = m.body_to_local(&Se3::IDENTITY);
        assert!(m
            .covariance(&stats([[0.0; 6]; 6], 1.0), &Se3::IDENTITY, &p)
            .is_none());
        let mut h = [[0.0f32; 6]; 6];
        for i in 0..6 {
            h[i][i] = 1.0;
        }
        assert!(m
            .covariance(&stats(h, f32::INFINITY), &Se3::IDENTITY, &p)
            .is_none());
    }
}
