//! The rotation group SO(3) and rigid-motion group SE(3) in `f32`.
//!
//! Tangent vectors of SE(3) are ordered `xi = (rho, phi)`: translation part first, then
//! rotation, as in Sophus and Barfoot's book. `exp` maps a twist to a transform and `log`
//! is its inverse (for rotation angles in `[0, pi]`). Every formula with a `0/0` limit has
//! a Taylor branch chosen for `f32`, so the functions are accurate at and near zero.
//!
//! Naming: a transform `a_to_b` maps coordinates in frame `a` to frame `b`
//! (`p_b = a_to_b * p_a`).

use crate::math::{Mat3, Vec3};
use core::ops::Mul;

/// A twist `(rho, phi)`: translation part, then rotation part.
pub type Twist = [f32; 6];

/// The skew-symmetric matrix `[v]x`, so that `hat(v) * w == v.cross(w)`.
pub fn hat(v: Vec3) -> Mat3 {
    Mat3([[0.0, -v.z, v.y], [v.z, 0.0, -v.x], [-v.y, v.x, 0.0]])
}

/// The inverse of [`hat`]: the vector of a skew-symmetric matrix (the antisymmetric part is used).
pub fn vee(m: &Mat3) -> Vec3 {
    Vec3::new(
        0.5 * (m.0[2][1] - m.0[1][2]),
        0.5 * (m.0[0][2] - m.0[2][0]),
        0.5 * (m.0[1][0] - m.0[0][1]),
    )
}

/// Coefficients `(sin(t)/t, (1 - cos(t))/t^2, (t - sin(t))/t^3)` of the SO(3)/SE(3) series, stable near 0.
fn series(theta: f32) -> (f32, f32, f32) {
    let t2 = theta * theta;
    let a = if theta < 1e-2 {
        1.0 - t2 / 6.0
    } else {
        libm::sinf(theta) / theta
    };
    // 1 - cos t = 2 sin^2(t/2) avoids cancellation for small t.
    let b = if theta < 1e-3 {
        0.5 - t2 / 24.0
    } else {
        let s = libm::sinf(0.5 * theta);
        2.0 * s * s / t2
    };
    let c = if theta < 0.5 {
        1.0 / 6.0 - t2 / 120.0 + t2 * t2 / 5040.0
    } else {
        (theta - libm::sinf(theta)) / (t2 * theta)
    };
    (a, b, c)
}

/// A rotation, stored as an orthonormal matrix.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct So3 {
    /// The rotation matrix.
    pub matrix: Mat3,
}

impl So3 {
    /// The identity rotation.
    pub const IDENTITY: So3 = So3 {
        matrix: Mat3::IDENTITY,
    };

    /// The rotation `exp(hat(phi))` (Rodrigues' formula).
    pub fn exp(phi: Vec3) -> So3 {
        let theta = phi.norm();
        let (a, b, _) = series(theta);
        let k = hat(phi);
        So3 {
            matrix: Mat3::IDENTITY + k.scale(a) + (k * k).scale(b),
        }
    }

    /// The rotation vector of `self`, with angle in `[0, pi]`.
    ///
    /// Computed through the unit quaternion (Shepperd's method), which is well conditioned
    /// for every angle including 0 and pi.
    pub fn log(&self) -> Vec3 {
        let (w, v) = self.quaternion();
        let vn = v.norm();
        if vn < 1e-7 {
            // theta ~ 2 |v| / w; also covers the identity exactly.
            return v * (2.0 / w);
        }
        // Pick the representative with w >= 0 so the angle is in [0, pi].
        let (w, v) = if w < 0.0 { (-w, -v) } else { (w, v) };
        let theta = 2.0 * libm::atan2f(vn, w);
        v * (theta / vn)
    }

    /// The unit quaternion `(w, (x, y, z))` of this rotation.
    pub fn quaternion(&self) -> (f32, Vec3) {
        let m = &self.matrix.0;
        let tr = self.matrix.trace();
        let (w, x, y, z);
        if tr > m[0][0] && tr > m[1][1] && tr > m[2][2] {
            let s = 2.0 * libm::sqrtf(1.0 + tr);
            w = 0.25 * s;
            x = (m[2][1] - m[1][2]) / s;
            y = (m[0][2] - m[2][0]) / s;
            z = (m[1][0] - m[0][1]) / s;
        } else if m[0][0] > m[1][1] && m[0][0] > m[2][2] {
            let s = 2.0 * libm::sqrtf(1.0 + m[0][0] - m[1][1] - m[2][2]);
            w = (m[2][1] - m[1][2]) / s;
            x = 0.25 * s;
            y = (m[0][1] + m[1][0]) / s;
            z = (m[0][2] + m[2][0]) / s;
        } else if m[1][1] > m[2][2] {
            let s = 2.0 * libm::sqrtf(1.0 + m[1][1] - m[0][0] - m[2][2]);
            w = (m[0][2] - m[2][0]) / s;
            x = (m[0][1] + m[1][0]) / s;
            y = 0.25 * s;
            z = (m[1][2] + m[2][1]) / s;
        } else {
            let s = 2.0 * libm::sqrtf(1.0 + m[2][2] - m[0][0] - m[1][1]);
            w = (m[1][0] - m[0][1]) / s;
            x = (m[0][2] + m[2][0]) / s;
            y = (m[1][2] + m[2][1]) / s;
            z = 0.25 * s;
        }
        let n = libm::sqrtf(w * w + x * x + y * y + z * z);
        (w / n, Vec3::new(x / n, y / n, z / n))
    }

    /// The rotation of the unit quaternion `(w, v)` (normalised first).
    pub fn from_quaternion(w: f32, v: Vec3) -> So3 {
        let n = libm::sqrtf(w * w + v.norm_squared());
        let (w, x, y, z) = (w / n, v.x / n, v.y / n, v.z / n);
        So3 {
            matrix: Mat3([
                [
                    1.0 - 2.0 * (y * y + z * z),
                    2.0 * (x * y - w * z),
                    2.0 * (x * z + w * y),
                ],
                [
                    2.0 * (x * y + w * z),
                    1.0 - 2.0 * (x * x + z * z),
                    2.0 * (y * z - w * x),
                ],
                [
                    2.0 * (x * z - w * y),
                    2.0 * (y * z + w * x),
                    1.0 - 2.0 * (x * x + y * y),
                ],
            ]),
        }
    }

    /// The inverse (transpose).
    pub fn inverse(&self) -> So3 {
        So3 {
            matrix: self.matrix.transpose(),
        }
    }

    /// Rotation angle in radians, in `[0, pi]`.
    pub fn angle(&self) -> f32 {
        self.log().norm()
    }

    /// Re-orthonormalises the matrix (through its quaternion), removing accumulated round-off.
    pub fn normalized(&self) -> So3 {
        let (w, v) = self.quaternion();
        So3::from_quaternion(w, v)
    }

    /// The left Jacobian of SO(3), `J(phi)`, also the `V` matrix of SE(3)'s exp.
    pub fn left_jacobian(phi: Vec3) -> Mat3 {
        let theta = phi.norm();
        let (_, b, c) = series(theta);
        let k = hat(phi);
        Mat3::IDENTITY + k.scale(b) + (k * k).scale(c)
    }

    /// The inverse of [`So3::left_jacobian`].
    pub fn left_jacobian_inverse(phi: Vec3) -> Mat3 {
        let theta = phi.norm();
        let k = hat(phi);
        // (1 - theta sin(theta) / (2 (1 - cos(theta)))) / theta^2, with its series near 0.
        let d = if theta < 0.5 {
            let t2 = theta * theta;
            1.0 / 12.0 + t2 / 720.0 + t2 * t2 / 30240.0
        } else {
            let half = 0.5 * theta;
            (1.0 - half * libm::cosf(half) / libm::sinf(half)) / (theta * theta)
        };
        Mat3::IDENTITY + k.scale(-0.5) + (k * k).scale(d)
    }
}

impl Mul for So3 {
    type Output = So3;
    fn mul(self, o: So3) -> So3 {
        So3 {
            matrix: self.matrix * o.matrix,
        }
    }
}

impl Mul<Vec3> for So3 {
    type Output = Vec3;
    fn mul(self, v: Vec3) -> Vec3 {
        self.matrix * v
    }
}

/// A rigid transform `p -> R p + t`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Se3 {
    /// Rotation part.
    pub rotation: So3,
    /// Translation part.
    pub translation: Vec3,
}

impl Default for Se3 {
    fn default() -> Self {
        Se3::IDENTITY
    }
}

impl Se3 {
    /// The identity transform.
    pub const IDENTITY: Se3 = Se3 {
        rotation: So3::IDENTITY,
        translation: Vec3::ZERO,
    };

    /// Builds a transform from its parts.
    pub fn new(rotation: So3, translation: Vec3) -> Se3 {
        Se3 {
            rotation,
            translation,
        }
    }

    /// The transform `exp(xi^)` of a twist `xi = (rho, phi)`.
    pub fn exp(xi: &Twist) -> Se3 {
        let rho = Vec3::new(xi[0], xi[1], xi[2]);
        let phi = Vec3::new(xi[3], xi[4], xi[5]);
        Se3 {
            rotation: So3::exp(phi),
            translation: So3::left_jacobian(phi) * rho,
        }
    }

    /// The twist of this transform (rotation angle in `[0, pi]`).
    pub fn log(&self) -> Twist {
        let phi = self.rotation.log();
        let rho = So3::left_jacobian_inverse(phi) * self.translation;
        [rho.x, rho.y, rho.z, phi.x, phi.y, phi.z]
    }

    /// The inverse transform.
    pub fn inverse(&self) -> Se3 {
        let r = self.rotation.inverse();
        Se3 {
            rotation: r,
            translation: -(r * self.translation),
        }
    }

    /// Applies the transform to a point.
    pub fn transform(&self, p: Vec3) -> Vec3 {
        self.rotation * p + self.translation
    }

    /// The 6x6 adjoint: `self * exp(xi) * self^-1 == exp(adjoint() * xi)`.
    pub fn adjoint(&self) -> [[f32; 6]; 6] {
        let r = self.rotation.matrix;
        let tr = hat(self.translation) * r;
        let mut a = [[0.0f32; 6]; 6];
        for i in 0..3 {
            for j in 0..3 {
                a[i][j] = r.0[i][j];
                a[i][j + 3] = tr.0[i][j];
                a[i + 3][j + 3] = r.0[i][j];
            }
        }
        a
    }

    /// The derivative of `exp(xi) * p` with respect to `xi` at `xi = 0`: `[I | -hat(p)]` (3 x 6).
    pub fn point_jacobian(p: Vec3) -> [[f32; 6]; 3] {
        [
            [1.0, 0.0, 0.0, 0.0, p.z, -p.y],
            [0.0, 1.0, 0.0, -p.z, 0.0, p.x],
            [0.0, 0.0, 1.0, p.y, -p.x, 0.0],
        ]
    }

    /// Translation norm (metres, for metric depth).
    pub fn translation_norm(&self) -> f32 {
        self.translation.norm()
    }

    /// Rotation angle in radians.
    pub fn rotation_angle(&self) -> f32 {
        self.rotation.angle()
    }

    /// Re-orthonormalises the rotation.
    pub fn normalized(&self) -> Se3 {
        Se3 {
            rotation: self.rotation.normalized(),
            translation: self.translation,
        }
    }

    /// True when every element is finite.
    pub fn is_finite(&self) -> bool {
        self.rotation.matrix.is_finite() && self.translation.is_finite()
    }
}

impl Mul for Se3 {
    type Output = Se3;
    fn mul(self, o: Se3) -> Se3 {
        Se3 {
            rotation: self.rotation * o.rotation,
            translation: self.rotation * o.translation + self.translation,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_util::Rng;

    fn close_mat(a: &Mat3, b: &Mat3, tol: f32) -> bool {
        a.0.iter()
            .flatten()
            .zip(b.0.iter().flatten())
            .all(|(x, y)| (x - y).abs() <= tol)
    }

    fn close_se3(a: &Se3, b: &Se3, tol: f32) -> bool {
        close_mat(&a.rotation.matrix, &b.rotation.matrix, tol)
            && (a.translation - b.translation).norm() <= tol
    }

    fn random_twist(rng: &mut Rng, scale_t: f32, max_angle: f32) -> Twist {
        let axis = Vec3::new(rng.normal(), rng.normal(), rng.normal());
        let axis = axis * (1.0 / axis.norm());
        let phi = axis * (rng.uniform() * max_angle);
        [
            rng.normal() * scale_t,
            rng.normal() * scale_t,
            rng.normal() * scale_t,
            phi.x,
            phi.y,
            phi.z,
        ]
    }

    #[test]
    fn hat_vee_are_inverse_and_hat_is_cross() {
        let mut rng = Rng::new(1);
        for _ in 0..100 {
            let v = Vec3::new(rng.normal(), rng.normal(), rng.normal());
            let w = Vec3::new(rng.normal(), rng.normal(), rng.normal());
            assert_eq!(vee(&hat(v)), v);
            assert!((hat(v) * w - v.cross(w)).norm() < 1e-6);
        }
    }

    #[test]
    fn exp_log_round_trip_everywhere() {
        let mut rng = Rng::new(2);
        // Generic, tiny, and near-pi angles.
        for &max_angle in &[3.0f32, 1e-6, 1e-3, 0.4, 0.6] {
            for _ in 0..200 {
                let xi = random_twist(&mut rng, 1.0, max_angle);
                let back = Se3::exp(&xi).log();
                for k in 0..6 {
                    assert!(
                        (xi[k] - back[k]).abs() < 2e-5 * (1.0 + xi[k].abs()),
                        "{xi:?} -> {back:?}"
                    );
                }
            }
        }
        for _ in 0..200 {
            let mut xi = random_twist(&mut rng, 1.0, 1.0);
            let n = Vec3::new(xi[3], xi[4], xi[5]).norm();
            let target = core::f32::consts::PI - 1e-3 * rng.uniform();
            for v in &mut xi[3..] {
                *v *= target / n;
            }
            let t = Se3::exp(&xi);
            assert!(close_se3(&Se3::exp(&t.log()), &t, 5e-5));
        }
        assert_eq!(Se3::IDENTITY.log(), [0.0; 6]);
    }

    #[test]
    fn group_laws() {
        let mut rng = Rng::new(3);
        for _ in 0..200 {
            let a = Se3::exp(&random_twist(&mut rng, 1.0, 3.0));
            let b = Se3::exp(&random_twist(&mut rng, 1.0, 3.0));
            let c = Se3::exp(&random_twist(&mut rng, 1.0, 3.0));
            assert!(close_se3(&(a * a.inverse()), &Se3::IDENTITY, 1e-5));
            assert!(close_se3(&((a * b) * c), &(a * (b * c)), 1e-5));
            let p = Vec3::new(rng.normal(), rng.normal(), rng.normal());
            assert!(((a * b).transform(p) - a.transform(b.transform(p))).norm() < 1e-5);
            let r = a.rotation.matrix * a.rotation.matrix.transpose();
            assert!(close_mat(&r, &Mat3::IDENTITY, 1e-5));
        }
    }

    #[test]
    fn adjoint_moves_twists_through_transforms() {
        let mut rng = Rng::new(4);
        for _ in 0..200 {
            let t = Se3::exp(&random_twist(&mut rng, 1.0, 3.0));
            let xi = random_twist(&mut rng, 0.3, 0.5);
            let ad = t.adjoint();
            let mut axi = [0.0f32; 6];
            for i in 0..6 {
                for j in 0..6 {
                    axi[i] += ad[i][j] * xi[j];
                }
            }
            let lhs = t * Se3::exp(&xi) * t.inverse();
            assert!(close_se3(&lhs, &Se3::exp(&axi), 2e-5));
        }
    }

    #[test]
    fn jacobians_match_numeric_differences() {
        let mut rng = Rng::new(5);
        for _ in 0..50 {
            let p = Vec3::new(rng.normal(), rng.normal(), rng.normal() + 3.0);
            let j = Se3::point_jacobian(p);
            let h = 1e-3f32;
            for k in 0..6 {
                let mut xp = [0.0f32; 6];
                xp[k] = h;
                let mut xm = [0.0f32; 6];
                xm[k] = -h;
                let d = (Se3::exp(&xp).transform(p) - Se3::exp(&xm).transform(p)) * (0.5 / h);
                for (row, dv) in j.iter().zip(d.to_array()) {
                    assert!((row[k] - dv).abs() < 2e-3, "col {k}: {} vs {dv}", row[k]);
                }
            }
            // Left Jacobian: exp(phi + d) ~ exp(J d) exp(phi).
            let phi = Vec3::new(rng.normal(), rng.normal(), rng.normal()) * 0.7;
            let jl = So3::left_jacobian(phi);
            let d = Vec3::new(rng.normal(), rng.normal(), rng.normal()) * 1e-3;
            let lhs = So3::exp(phi + d);
            let rhs = So3::exp(jl * d) * So3::exp(phi);
            assert!(close_mat(&lhs.matrix, &rhs.matrix, 1e-5));
            let inv = So3::left_jacobian_inverse(phi) * jl;
            assert!(close_mat(&inv, &Mat3::IDENTITY, 1e-5));
        }
    }

    #[test]
    fn quaternion_round_trip() {
        let mut rng = Rng::new(6);
        for _ in 0..200 {
            let r = So3::exp(Vec3::new(rng.normal(), rng.normal(), rng.normal()));
            let (w, v) = r.quaternion();
            assert!(close_mat(
                &So3::from_quaternion(w, v).matrix,
                &r.matrix,
                1e-5
            ));
        }
    }
}
